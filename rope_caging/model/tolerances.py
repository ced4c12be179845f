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
    # rounds in a row in which Newton spends its whole budget on a sleeve that then does not
    # change, after which the rope does not converge: a rope run through many vertices whose
    # crossings creep a micrometre from them (a single view's guessed surface) shortens by
    # microns a round until max_stretch_rounds. On 12 of the bench's 13 models, 6 generated
    # solids, 8 household meshes and their 48 scans no ring that converged had more than 5 such
    # rounds in a row; the stalled ones had 1554-1996.
    "capped_rounds": 50,
    "newton_round": 100,  # Newton's iterations a round once the sleeve has settled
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
CAPPED = int(TOL["capped_rounds"])
NEWTON_ROUND = int(TOL["newton_round"])
CERTIFICATE_TOL = TOL["certificate"]
