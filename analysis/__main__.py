"""``python -m analysis PATH [--out DIR]`` -- see :mod:`analysis.report`."""

import sys

from analysis.report import main

if __name__ == "__main__":
    sys.exit(main())
