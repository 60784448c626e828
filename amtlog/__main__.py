"""``python -m amtlog``: the same as the ``amtlog`` command."""

from amtlog.cli import main

if __name__ == "__main__":
    main()
