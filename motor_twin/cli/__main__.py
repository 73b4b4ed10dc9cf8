"""``python -m motor_twin.cli ...``: the same command as the ``motor-twin`` script."""

import sys

from motor_twin.cli import main

sys.exit(main())
