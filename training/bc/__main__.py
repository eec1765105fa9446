"""``python -m training.bc``: behavioural cloning: fit and save the nets (:mod:`training.bc.pipeline`)."""

from training.bc.pipeline import main

raise SystemExit(main())
