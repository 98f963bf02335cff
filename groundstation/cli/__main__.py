"""`python -m groundstation.cli`: the same as the `boxfish` entry point."""

import sys

from groundstation.cli import main

sys.exit(main())
