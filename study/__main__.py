"""``python -m study`` is the ``topomod`` command."""

import sys

from study.cli import main

sys.exit(main())
