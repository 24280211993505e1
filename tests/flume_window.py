"""A coarse window of the gravel flume with freshly placed grains, for tests that need a short
coupled run with every part (grains in contact, the rough fixed bed, the free surface, inflow and
outflow) but not the shipped settled bed (which needs the whole 1.2 m flume)."""

from __future__ import annotations

import re
from pathlib import Path

CASES = Path(__file__).resolve().parents[1] / "cases"

#: Overrides of the window: 0.6 x 0.3 x 0.36 m at 0.03 m cells, about 35 grains in a 3 cm layer.
WINDOW = (
    "domain.cell_size=0.03",
    "domain.upper=[0.6, 0.3, 0.36]",
    "contact.normal_stiffness=2.0e4",
    "boundaries.x_min={ type = \"inflow\", velocity = 2.0, depth = 0.24 }",
    "fluid.water_depth=0.24",
    "fluid.initial_velocity=[2.0, 0.0, 0.0]",
)


def window_case_text() -> str:
    """``cases/gravel_flume.toml`` with random placement (``grains.packing_height``) instead of the bed,
    no slope and the initial velocity from the floor up."""
    text = (CASES / "gravel_flume.toml").read_text()
    placed = 'packing_height = 0.03\nregion = { lower = [0.0, 0.0, 0.03], upper = [0.6, 0.3, 0.33] }'
    text = re.sub(r"(?m)^initial = \{.*\}$", placed, text)
    # the window's flow is its own (WINDOW): horizontal, moving from the floor up
    return re.sub(r"(?m)^(slope|initial_velocity_above) = .*$\n", "", text)


def write_window_case(folder: Path) -> Path:
    """Write the window's case file into ``folder`` (overrides still to be applied: :data:`WINDOW`)."""
    path = Path(folder) / "flume_window.toml"
    path.write_text(window_case_text())
    return path
