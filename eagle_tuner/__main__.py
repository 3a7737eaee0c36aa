import sys

from eagle_tuner.cli import main

sys.exit(main())
