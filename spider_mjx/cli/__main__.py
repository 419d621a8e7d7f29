"""``python -m spider_mjx.cli``: the ``spider-mjx`` command."""

import sys

from spider_mjx.cli import main

sys.exit(main())
