"""``python -m iiir.cli``: the command line."""

import sys

from iiir.cli import main

sys.exit(main())
