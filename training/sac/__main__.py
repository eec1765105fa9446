"""``python -m training.sac``: SAC training of both agents: new run or resume (:mod:`training.sac.run`)."""

from training.sac.run import main

raise SystemExit(main())
