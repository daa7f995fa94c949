"""``python -m hopftrack``: the command line."""

import sys

from hopftrack.cli import main

sys.exit(main())
