"""Write fig11_mimc_expected.csv: the fig11/MIMC output from the analytic closed loop.

With a matched model, the M-IMC loop of the paper's eq. 6 has the sensitivity
S = alpha s / (alpha s + 1), so a disturbance pulse d of 1 um on [20, 40) s at the output gives
y(t) = exp(-(t - 20)/alpha) - exp(-(t - 40)/alpha) (each term from its edge on), alpha = 2 s.
The file is an independent expectation: nothing of pza-cosim computes it.
"""
from pathlib import Path

import numpy as np

ALPHA, UNIT = 2.0, 1e-6


def main(path=Path(__file__).with_name("fig11_mimc_expected.csv")) -> Path:
    t = np.round(np.arange(0.0, 60.0 + 1e-9, 0.1), 10)
    y = (np.where(t >= 20, np.exp(-(t - 20) / ALPHA), 0.0)
         - np.where(t >= 40, np.exp(-(t - 40) / ALPHA), 0.0)) * UNIT
    lines = ["# fig11/MIMC: y = S d, S = alpha s/(alpha s + 1), alpha = 2 s, d = 1 um on "
             "[20, 40) s (make_expected.py)", "time,output.y"]
    lines += [f"{a:.10g},{b:.10g}" for a, b in zip(t, y)]
    path.write_text("\n".join(lines) + "\n")
    return path


if __name__ == "__main__":
    print(main())
