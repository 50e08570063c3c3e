"""``python -m legible_nav ...``."""

import sys

from legible_nav.cli import main


sys.exit(main())
