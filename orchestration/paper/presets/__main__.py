"""``python -m orchestration.paper.presets``: re-make realistic_actuator.json (steady Dahl, fitted
to the Bouc-Wen stack's loop) and bouc_wen_stack.json (issue 23 item 3)."""
import json

from orchestration.paper.presets import make_stack_presets

print(json.dumps(make_stack_presets(), indent=2, default=str))
