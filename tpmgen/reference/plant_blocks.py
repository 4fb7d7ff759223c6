"""The simulated plant's formula blocks, evaluated with the C's operations (tpmgen.model.numeric),
shared by the reference plant (tpmgen.reference.plant) and its coupled dynamics
(tpmgen.reference.coupling)."""

from __future__ import annotations

import functools

from tpmgen.model import numeric
from tpmgen.symbolic import pneumatics as pn

_BLOCKS: dict = {}


def shared_blocks(rig):
    """The plant's blocks and its subsonic flow, by the gas they bake in (k, R): the rest of
    the rig reaches them as run-time parameters, so the rigs of a sweep share one build."""
    from tpmgen.model.formulas import flow_subsonic_block, named_constants, plant_blocks

    from tpmgen.symbolic import kinematics as sk

    key = (float(rig.pneumatics.specific_heat_ratio), float(rig.pneumatics.gas_constant_j_per_kg_k),
           tuple(sorted((s.name, float(v)) for s, v in named_constants(rig).items())),
           tuple(rig.geometry.actuator_angles_deg),     # the coupling's geometry is baked in
           tuple(sorted((s.name, float(v)) for s, v in sk.constants(rig).items())))
    if key not in _BLOCKS:
        subsonic = numeric.block_function(flow_subsonic_block(rig), scalar=True)
        _BLOCKS[key] = ({b.name: b for b in plant_blocks(rig)},
                        {pn.flow_subsonic_fn.__name__: lambda p: subsonic(p)[0]})
    return _BLOCKS[key]


@functools.lru_cache(maxsize=48)
def bound_functions(rig, axis_values):
    """The plant's scalar functions (tpmgen.reference.plant._functions) with the rig's
    parameters and ``axis_values`` (field name, value) bound, the supply at the valves free."""
    from tpmgen.model.formulas import plant_parameter_values

    blocks, called = shared_blocks(rig)
    params = {**plant_parameter_values(rig), **dict(axis_values)}
    # The supply pressure at the valves is a state of the plant (supply droop): passed, not bound.
    at_valves = {k: v for k, v in params.items() if k != "P_s"}

    def fn(name, functions=None, bound=params):
        return numeric.block_function(blocks[name], scalar=True, functions=functions, bound=bound)

    return (fn("plant_mode_rates_expr", called, at_valves), fn("plant_stick_expr"), fn("plant_dead_zone_edges_expr"),
            fn("plant_spool_edges_along_expr"), fn("plant_latency_split_expr"),
            fn("plant_leak_rates_expr", None, at_valves), fn("plant_supply_flow_expr", called, at_valves),
            fn("plant_supply_update_expr"), fn("plant_sensor_filter_expr"), fn("plant_sample_lag_expr"),
            fn("plant_stop_margin_expr"), fn("plant_stop_gap_expr"), fn("plant_supply_ramp_update_expr"))
