"""`python -m jaxengine ...`: the same as the `jaxengine` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
