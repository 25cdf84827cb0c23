"""``python -m archipel``: the command line."""

from archipel.cli.main import main

if __name__ == "__main__":
    main(prog_name="archipel")
