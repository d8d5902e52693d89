"""The ``python -m hil`` commands: ``booster-node``, ``hub`` (until the mjcoop CLI carries
``mjcoop hil``) and ``attack``.

``attack`` runs a spoofer, duplicator or flooder on a shared bus, for trying the receiver."""

import sys

from .hub import main_hub
from .node import main_booster_node


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "booster-node":
        return main_booster_node(argv[1:])
    if argv and argv[0] == "hub":
        return main_hub(argv[1:])
    if argv and argv[0] == "attack":
        from .attacks import main_attack  # lazy: start-up time

        return main_attack(argv[1:])
    sys.stderr.write("usage: python -m hil {booster-node,hub,attack} [options]\n")
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
