"""``python -m qjulia.cli``: the command line."""
from .main import command

command()
