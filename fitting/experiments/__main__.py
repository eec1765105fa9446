"""``python -m fitting.experiments``: the crossing experiments (:mod:`fitting.experiments.command`)."""

from fitting.experiments.command import main

raise SystemExit(main())
