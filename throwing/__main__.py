"""``python -m throwing``: the command line (the entry point of an executable; it imports the
application layer above this package, which nothing in the package itself does)."""

import sys

from app.cli import main

sys.exit(main())
