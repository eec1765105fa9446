"""``python -m pedmujoco.record``: the old command path of the recordings; it says where they went.

The recording itself is :mod:`pedmujoco.views.record`."""

if __name__ == "__main__":  # the command line moved up a layer (issue 13): say where, do nothing
    raise SystemExit("error: python -m pedmujoco.record moved to python -m training.views record "
                     "(same options; it loads runs, which is training's job); nothing was done")
