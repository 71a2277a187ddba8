"""``python -m wmr_cosim.cli``: the ``wmr-cosim`` command without its console script."""
import sys

from wmr_cosim.cli import main

sys.exit(main())
