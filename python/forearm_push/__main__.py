"""``python -m forearm_push``."""

import sys

from forearm_push.cli import main

sys.exit(main())
