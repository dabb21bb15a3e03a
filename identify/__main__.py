"""``python -m identify`` (not built yet)."""

import sys


def main(argv=None):
    print("python -m identify: not built yet", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
