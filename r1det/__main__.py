import sys

from r1det.cli import main

sys.exit(main())
