import sys

from straw3d.cli import main

sys.exit(main())
