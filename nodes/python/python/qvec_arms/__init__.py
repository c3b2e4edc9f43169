"""qvec-arms for Python: the scenes as PettingZoo environments and the Q-vector operators.

    from qvec_arms import pot_lift_env, matrix_game_env, operators
    env = pot_lift_env(preset="case1")            # a pettingzoo.ParallelEnv of 2 arms
    obs, infos = env.reset(seed=0)                 # run seed 0's episode 0
    choice = operators.nash(q, operators.acting_key(seed=0, episode=0, step=0))

Built from the Rust crates by maturin (nodes/python; launch_scripts/setup_python.sh installs it
into the project's environment, .deps/venv).
"""

import os
from pathlib import Path

from . import _native  # noqa: E402

# The scenes load the repository's MJCF (qvec_scene::root: $QVEC_ROOT, else the folders above the
# executable, which for Python is the interpreter's). The package installed into the checkout's
# .deps/venv has the checkout above it; one installed elsewhere uses the checkout it was built
# from, if that is still there.
if "QVEC_ROOT" not in os.environ:
    for _up in list(Path(__file__).resolve().parents) + [Path(_native.built_from())]:
        if (_up / "assets" / "two_arm_lift.xml").is_file():
            os.environ["QVEC_ROOT"] = str(_up)
            break

import json as _json  # noqa: E402

from . import operators  # noqa: E402
from ._native import __version__, game_names, preset_names  # noqa: E402
from .env import QvecParallelEnv, matrix_game_env, pot_lift_env  # noqa: E402



def classify(bag, expect=None):
    """The behaviour classes of an evaluation bag's episodes (one of the runs', or one that
    ``QvecParallelEnv.record`` wrote) by the reproduction's classifier, as ``qvec classify BAG``
    prints them: a dict with the per-episode classes and the bag's behaviour. ``expect``: a cell
    of the reproduction's plan (``"case1-nash"``): the report adds its ``expected`` behaviour and
    whether the episodes ``pass``."""
    return _json.loads(_native.classify(str(bag), expect))


__all__ = ["classify", "QvecParallelEnv", "pot_lift_env", "matrix_game_env", "operators", "preset_names", "game_names", "__version__"]
