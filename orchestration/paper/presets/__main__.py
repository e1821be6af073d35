"""``python -m orchestration.paper.presets``: re-make realistic_actuator.json and its loop PNG."""
import json
from pathlib import Path

from orchestration.paper.presets import make_realistic, plot_realistic_loop

print(json.dumps(make_realistic(), indent=2, default=str))
print(plot_realistic_loop(Path(__file__).resolve().parents[3] / "docs"
                          / "realistic_actuator_loop.png"))
