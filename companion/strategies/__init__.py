"""Search strategies: the paper's gain-function search, the section 7.2 baselines, the covering
lanes and the map-driven tour over them."""

from companion.strategies.base import Mode, Searcher, StepInput, StepOutput
from companion.strategies.lanes import HexLaneSearch, TightLaneSearch, TourSearch
from companion.strategies.paper import PaperSearch
from companion.strategies.patterns import CoverageSearch, LawnmowerSearch

STRATEGIES: dict[str, type[Searcher]] = {
    "paper": PaperSearch,
    "coverage": CoverageSearch,
    "lawnmower": LawnmowerSearch,
    "hexlanes": HexLaneSearch,
    "tightlanes": TightLaneSearch,
    "tour": TourSearch,
}

DEFAULT_STRATEGY = "tour"
"""The strategy a mission flies unless told otherwise: the best measured on the Table 3 protocol
(see the README); ``paper`` is the paper's method, by name."""

__all__ = ["DEFAULT_STRATEGY", "STRATEGIES", "Mode", "Searcher", "StepInput", "StepOutput", "PaperSearch",
           "CoverageSearch", "LawnmowerSearch", "HexLaneSearch", "TightLaneSearch", "TourSearch"]
