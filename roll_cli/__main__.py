"""``python -m roll_cli``: the ``roll`` command."""

from roll_cli.cli.app import main

if __name__ == "__main__":
    main()
