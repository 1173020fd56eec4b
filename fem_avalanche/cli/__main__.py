"""python -m fem_avalanche.cli: the fem-avalanche command."""
import sys

from . import main

sys.exit(main())
