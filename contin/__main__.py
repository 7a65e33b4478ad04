"""``python -m contin ...``: the command line (:func:`contin.cli.main`)."""
import sys

from .cli import main

sys.exit(main())
