"""``python -m onboard`` / the ``onboard`` console script."""

from __future__ import annotations

import sys

from onboard.process import main as _main


def main() -> None:
    sys.exit(_main())


if __name__ == "__main__":
    main()
