"""``python -m qjulia.cli``: the command line."""
import sys

from .main import main

sys.exit(main())
