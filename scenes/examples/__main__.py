"""``python -m scenes.examples DEST``: write a loadable copy of the example scene."""

import sys

from . import write_example

if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m scenes.examples DEST_FOLDER")
    print(write_example(sys.argv[1]))
