"""``python -m jarfix.cli``: the command."""

import sys

from jarfix.cli import main

sys.exit(main())
