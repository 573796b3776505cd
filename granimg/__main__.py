"""``python -m granimg``: the ``granimg`` command."""

import sys

from granimg.cli import main

sys.exit(main())
