"""``python -m mphub_sym.cli``: the same as the ``mphub`` console script."""
import sys

from . import main

sys.exit(main())
