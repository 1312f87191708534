"""``python -m maglev_spd.cli``: the ``maglev-spd`` command."""

from maglev_spd.cli import main

if __name__ == "__main__":
    main()
