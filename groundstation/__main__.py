"""``python -m groundstation`` runs the ``gcs`` command line."""

from groundstation.cli import main

if __name__ == "__main__":
    main()
