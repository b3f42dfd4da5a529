"""Gait primitives of the two-tiered planner (sec. 2.7)."""
from .optimise import (DISSERTATION, KNOTS_PER_ROLL, GaitError, GaitPrimitive, GaitSpec, GridState,
                        Transition, apply_iso2, apply_primitive, build_problem, chain_moves, gait_dir,
                        gait_specs, identity_state, length_ratio, load_gait, optimise_primitive,
                        place_start_pose, prepend_transition, reflection_across, repo_root, save_gait,
                        spec_by_name, start_transition, transition_primitive, iso2)
from .optimise import __all__  # noqa: F401
