import sys

from shapeverse_warp.cli import main

sys.exit(main())
