"""``python -m ttjax ...``: the command line without the console script."""

from ttjax.cli import main

main()
