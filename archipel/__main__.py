"""``python -m archipel``: the command line."""

from archipel.cli.entry import main

if __name__ == "__main__":
    main()
