"""coupler: a numerical moving-bed flume for gravel-bed rivers.

Public facade: the case model, gravel grains, the results contract.
"""

from coupler.case import Case, load_case, loads_case
from coupler.errors import CaseError, CouplerError
from coupler.grains import Grain, GrainTemplate, grain_templates, thesis_classes

__all__ = [
    "Case",
    "CaseError",
    "CouplerError",
    "Grain",
    "GrainTemplate",
    "__version__",
    "grain_templates",
    "load_case",
    "loads_case",
    "thesis_classes",
]

__version__ = "0.1.0"
