"""``python -m pumactl`` runs the ``pumactl`` command."""

import sys

try:
    from pumactl.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command is still loading: one line, 130
    print("pumactl: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
