"""``python -m phenoskel``: the same command line as ``phenoskel``."""

from phenoskel.cli import main

main()
