"""``python -m orchestration.paper.presets``: re-make realistic_actuator.json (steady Dahl, fitted
to the Bouc-Wen stack's loop) and bouc_wen_stack.json (issue 23 item 3).

``python -m orchestration.paper.presets --plot PNG``: only draw both presets' loops, x(u) and
F_h(x) (``docs/stack_loops.png``), from the shipped JSON files."""
import argparse
import json

from orchestration.paper.presets import make_stack_presets, plot_realistic_loop

parser = argparse.ArgumentParser(prog="python -m orchestration.paper.presets")
parser.add_argument("--plot", metavar="PNG", help="draw the presets' loops to PNG instead of "
                    "re-making the presets")
args = parser.parse_args()
if args.plot:
    print(plot_realistic_loop(args.plot))
else:
    print(json.dumps(make_stack_presets(), indent=2, default=str))
