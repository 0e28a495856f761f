"""``python -m auv_hil.cli``: the ``auv-hil`` command."""

import sys

from auv_hil.cli import main

sys.exit(main())
