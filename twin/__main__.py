"""``python -m twin``: the ``twin`` command line."""

import sys

from twin.app.cli import main

sys.exit(main())
