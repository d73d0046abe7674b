"""``python -m pumactl`` runs the ``pumactl`` command."""

import sys

from pumactl.cli import main

sys.exit(main())
