import sys

from warpdem.cli import main

sys.exit(main())
