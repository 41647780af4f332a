"""``python -m kflog`` runs the command line."""

import sys

from kflog.cli import main

sys.exit(main())
