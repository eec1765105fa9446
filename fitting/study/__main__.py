"""``python -m fitting.study``: the paper's whole study as a Ray task graph (:mod:`fitting.study.run`)."""

from fitting.study.run import main

raise SystemExit(main())
