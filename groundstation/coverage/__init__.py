"""Group system, coverage: optimal placement of idle UAVs for events needing m UAVs
(report section III, Appendix A and B; ../shared/scenarios/FORMAT.md)."""
from groundstation.coverage.cost import CoverageProblem, Evaluation, cost, evaluate, gradient, ranks
from groundstation.coverage.optimise import optimise
from groundstation.coverage.result import CoverageResult
from groundstation.coverage.scenario import EventClass, FleetSpec, Scenario, load_scenario
from groundstation.coverage.table import CoverageTable

__all__ = ["CoverageProblem", "CoverageResult", "CoverageTable", "Evaluation", "EventClass",
           "FleetSpec", "Scenario", "cost", "evaluate", "gradient", "load_scenario", "optimise", "ranks"]
