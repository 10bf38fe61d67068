import sys

from raess.cli import main

sys.exit(main())
