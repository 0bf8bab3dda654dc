"""``python -m softkoop.cli``: the same command line as the ``softkoop`` script."""
from . import main

raise SystemExit(main())
