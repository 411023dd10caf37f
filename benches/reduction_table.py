"""Issue 25, measured: the reduction of a strictly proper model. Balanced truncation (the default
for D = 0: stays strictly proper), residualisation ("matchdc": DC gain exact, adds a D), and
residualisation with its D dropped (the issue's other candidate), at 3, 4 and 6 states, on the
TCLab fit with the defaults, the TCLab fit with white noise (whose reduction the summary rejects:
its full rational model is itself 11-21 % off), and the paper's G0 scenario. Prints the relative
H-inf error against eq. 19 on the model's frequency grid, the FIT of the reduced model's output
on the record (whole record, as fit_percent) and the relative DC-gain error.

    python benches/reduction_table.py
"""
import warnings, numpy as np, control, ctkrs
from ctkrs import datasets
from ctkrs.analysis import record_fit, frequency_grid
from ctkrs.metrics import relative_hinf
from ctkrs.reduction import balanced_reduction
warnings.simplefilter("ignore")
def rec(name):
    if name == "tclab": r = datasets.tclab_step(); return ctkrs.identify(r.t, r.y, r.input)
    if name == "tclab white": r = datasets.tclab_step(); return ctkrs.identify(r.t, r.y, r.input, noise="white")
    t, y, _ = datasets.paper_scenario(); return ctkrs.identify(t, y, ctkrs.Step(0.5, 1.25))
for name in ["tclab", "tclab white", "paper"]:
    m = rec(name); rm = m.rational_model(25); w = frequency_grid(m); ex = m.frequency_response(w)
    for k in (3, 4, 6):
        out = []
        for meth in ("truncate", "matchdc", "matchdc-D"):
            r = balanced_reduction(rm.ss, k, method="matchdc" if meth != "truncate" else "truncate")
            s = r.ss if meth != "matchdc-D" else control.StateSpace(r.ss.A, r.ss.B, r.ss.C, 0 * r.ss.D)
            g = np.array([complex(s(1j * x)) for x in w])
            out.append(f"{meth}: err {100*relative_hinf(g, ex):.3f} % FIT {record_fit(m, s):.2f} % DC {complex(s(0)).real/m.dc_gain-1:+.2e}")
        print(name, k, " | ".join(out))
