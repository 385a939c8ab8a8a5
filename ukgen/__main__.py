"""``python -m ukgen``."""
import sys

from ukgen.cli.main import main

sys.exit(main())
