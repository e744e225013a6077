import sys

from gyre_trainer.cli import main

sys.exit(main())
