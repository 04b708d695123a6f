"""The command line: argparse only; one module per subcommand, what they share in
:mod:`.common`, dispatch in :mod:`.main`. Subcommand modules never import each other."""
from .main import main

__all__ = ["main"]
