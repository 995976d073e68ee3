"""``python -m artisg``: the same as the ``artisg`` command."""

import sys

from artisg.cli.main import main

sys.exit(main())
