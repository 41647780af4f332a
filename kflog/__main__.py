"""``python -m kflog`` runs the command line."""

import sys

from kflog.app.cli import main

sys.exit(main())
