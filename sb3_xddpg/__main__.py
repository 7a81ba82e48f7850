"""``python -m sb3_xddpg train|enjoy|tune ...``: same as the ``xddpg`` console script."""

from sb3_xddpg.cli import main

if __name__ == "__main__":
    main()
