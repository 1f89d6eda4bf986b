"""``python -m app.cli``: the ``driftnav`` command."""

import sys

from app.cli import main

sys.exit(main())
