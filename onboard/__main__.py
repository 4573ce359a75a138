"""``python -m onboard`` / the ``onboard`` console script."""

from __future__ import annotations

from onboard.process import main as _main
from qball_common.quick_exit import quick_exit


def main() -> None:
    """The ``onboard`` program: :func:`onboard.process.main`, then the process ends without the
    interpreter's teardown (:mod:`qball_common.quick_exit`)."""
    quick_exit(_main())


if __name__ == "__main__":
    main()
