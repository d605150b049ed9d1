"""``python -m controller``: the controller node and the harness' processes
(`controller.cli.nodes`)."""

import sys

from controller.cli.nodes import main

if __name__ == "__main__":
    sys.exit(main())
