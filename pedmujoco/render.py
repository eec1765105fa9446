"""``python -m pedmujoco.render``: the old command path of the views; it says where they went.

The drawing itself is :mod:`pedmujoco.views.render`."""

if __name__ == "__main__":  # the command line moved up a layer (issue 13): say where, do nothing
    raise SystemExit("error: python -m pedmujoco.render moved to python -m training.views render "
                     "(same options; it loads runs, which is training's job); nothing was done")
