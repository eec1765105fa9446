"""``python -m fitting.study_publish``: the command path the docs use for
:mod:`fitting.study.publish` (a finished study copied into a committable layout)."""

if __name__ == "__main__":
    from fitting.study.publish import main

    raise SystemExit(main())
