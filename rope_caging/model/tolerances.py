"""The planner's numerical tolerances in one table (dimensionless unless marked).

Lengths marked "x h" are multiples of the mesh's mean edge length; "[rad]" are angles. Modules
import their values from here; numba kernels read the module-level names below at compile time.
"""
from __future__ import annotations

TOL: dict[str, float] = {
    # stretch (rope engine)
    "snap": 1e-11,  # crossing parameters this close to an edge end are moved onto the vertex
    "vertex": 1e-9,  # crossings this close to an edge end count as at the vertex
    # x mean segment length: a rope that stopped shortening short of its certificate has its
    # crossings this close to a vertex put on it (at most 3 times, then it did not converge)
    "active": 1e-6,
    # [rad] node-operator threshold, inside the certificate tolerance. Releasing a rope from a
    # vertex whose angle is pi - d shortens it by about rho * d^2 / 8: below ~1e-6 rad that is
    # under the round-off of the length and Newton would put the rope straight back.
    "angle": 1e-5,
    "newton_gradient": 1e-11,  # x h: Newton stops when every crossing's gradient is below this
    "stall_rounds": 30,  # rounds without any shortening after which a rope counts as converged
    # rank
    "certificate": 1e-4,  # [rad] DESIGN §1: equal-angle / vertex-angle condition at convergence
    # cage
    "family_length_rel": 1e-3,  # re-stretched perturbation of equal length (x ring length): neutral
    "family_chain_rel": 0.02,  # rings within this relative length may be one family
}

SNAP = TOL["snap"]
VTOL = TOL["vertex"]
ACTIVE = TOL["active"]
ANGLE_EPS = TOL["angle"]
STALL = int(TOL["stall_rounds"])
CERTIFICATE_TOL = TOL["certificate"]
