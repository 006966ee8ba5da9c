"""``python -m topomod`` is the ``topomod`` command."""

import sys

from topomod.study.cli import main

if __name__ == "__main__":  # the guard the spawned worker processes of --workers need
    sys.exit(main())
