"""``python -m uhi_sim`` = the ``uhi-sim`` command."""

from uhi_sim.cli import main

if __name__ == "__main__":
    main()
