"""`python -m mimictouch_drake.cli`: the `mimictouch` command."""

import sys

from mimictouch_drake.cli.app import main

sys.exit(main())
