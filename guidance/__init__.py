"""usv-intercept guidance core: pure math, no I/O, no clock (DESIGN sec. 1-3)."""

from .errors import GuidanceError
from .geometry import Boundary, Region
from .margin import (
    PIECE_SLACK,
    escape_margin,
    escape_margin_batch,
    margin_error_bound_m,
    side_maxima,
    side_maxima_batch,
)
from .paper_law import paper_law, paper_law_batch
from .team import TIE_TOL_M, static_barrier

__all__ = [
    "GuidanceError",
    "Boundary",
    "Region",
    # margin (eq. 6, 10)
    "side_maxima",
    "escape_margin",
    "side_maxima_batch",
    "escape_margin_batch",
    "margin_error_bound_m",
    "PIECE_SLACK",
    # paper law (eq. 7 / 17); the static barrier and the tie tolerance (guidance.team)
    "paper_law",
    "paper_law_batch",
    "static_barrier",
    "TIE_TOL_M",
]

# certified law, attackers, simulator (DESIGN sec. 3)
from .attackers import ATTACKERS, make_attacker  # noqa: E402
from .certified import (certificate, certified_law, certified_patrol_targets,  # noqa: E402
                        team_size_certified, team_size_paper_claim, team_size_static, threat_point)
from .sim import LAWS, simulate, simulate_batch  # noqa: E402

__all__ += ["ATTACKERS", "make_attacker", "certificate", "certified_law", "certified_patrol_targets",
            "team_size_certified", "team_size_paper_claim", "team_size_static", "threat_point",
            "LAWS", "simulate", "simulate_batch"]
