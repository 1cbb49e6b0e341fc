"""`python -m adaptive_tracking` runs the CLI."""

import sys

from adaptive_tracking.cli import main

sys.exit(main())
