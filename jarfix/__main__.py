"""``python -m jarfix``: the command."""

import sys

from jarfix.cli import main

sys.exit(main())
