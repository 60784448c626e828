"""The slipping phases of a simulation's start-ups as the load-model fits take them
(:class:`amtlog.estimate.loadmodel.Slip`): the tests of the C fits and of the numpy stacks."""

from __future__ import annotations

from amtlog import estimate, units
from amtlog.config import Bed
from amtlog.estimate import joint, loadmodel, readings
from amtlog.segment import find_startups
from amtlog.simulate import Simulation, to_recording


def slips_of(sim: Simulation, bed: Bed) -> list[loadmodel.Slip]:
    """Each start-up's readings up to shortly before lock-up, its clutch stream and curve,
    gain, instants and position noise, as :func:`amtlog.estimate.joint.joint_fit` lays them."""
    rec = to_recording(sim)
    out = []
    for s in find_startups(rec, bed):
        assert s.t_half_engagement_s is not None and s.t_lockup_s is not None
        ratio, eta = bed.ratios[s.gear], bed.efficiency[s.gear]
        r = readings.output_speed_readings_numpy(rec, bed, ratio, s.t_start_s, s.t_end_s)
        r = r.upto(s.t_lockup_s - joint.LOCK_MARGIN_S)
        xs = rec.streams[units.CLUTCH_POSITION]
        sigma = estimate.position_noise_mm(xs, s.t_half_engagement_s - 1.0, s.t_lockup_s)
        t_half = s.t_half_engagement_s
        out.append(loadmodel.Slip(r, xs, bed.clutch, eta * ratio, t_half, s.t_start_s, sigma))
    return out
