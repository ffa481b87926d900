"""`python -m isg_hil.cli`: the `isg-hil` command."""

import sys

from isg_hil.cli import main

sys.exit(main())
