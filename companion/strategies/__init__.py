"""Search strategies: the paper's gain-function search and the section 7.2 baselines."""

from companion.strategies.base import Mode, Searcher, StepInput, StepOutput
from companion.strategies.paper import PaperSearch
from companion.strategies.patterns import CoverageSearch, LawnmowerSearch

STRATEGIES: dict[str, type[Searcher]] = {
    "paper": PaperSearch,
    "coverage": CoverageSearch,
    "lawnmower": LawnmowerSearch,
}

__all__ = ["STRATEGIES", "Mode", "Searcher", "StepInput", "StepOutput", "PaperSearch",
           "CoverageSearch", "LawnmowerSearch"]
