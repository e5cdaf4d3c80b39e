import sys

from uav_marl.cli import main

sys.exit(main())
