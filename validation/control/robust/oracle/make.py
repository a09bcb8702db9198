"""Writes one scenario per chosen plant of the robustness sweep: paper-step's
run (1200 s) on that plant's drawn parameters and seed, read from
../mpc/summary.csv, and prints each plant's run, 0.45 x its paper-PI
transient max - min (the band run.sh gives the MPC) and that spread.

    python3 make.py OUTDIR RUN [RUN ...]
"""
import csv
import pathlib
import sys

here = pathlib.Path(__file__).resolve().parent
ref = {int(r['run']): r for r in csv.DictReader(open(here.parent / 'mpc' / 'summary.csv'))}
base = (here.parents[3] / 'scenarios' / 'paper-step.toml').read_text()
out = pathlib.Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
for n in [int(x) for x in sys.argv[2:]]:
    r = ref[n]
    s = base.replace('name = "paper-step"', f'name = "plant{n}"')
    s = s.replace('gain_w = 1.0', 'gain_w = ' + r['patches.gain_w'])
    s = s.replace('sink_conductance_w_per_m2_k = 200.0',
                  'sink_conductance_w_per_m2_k = ' + r['patches.sink_conductance_w_per_m2_k'])
    s = s.replace('loss_w_per_m2_k = 10.0', 'loss_w_per_m2_k = ' + r['losses.loss_w_per_m2_k'])
    s = s.replace('duration_s = 1800.0', 'duration_s = 1200.0')
    s = s.replace('field_interval_s = 60.0', f"field_interval_s = 60.0\nseed = {r['seed']}")
    s += f"\n[material]\nconductivity_w_per_m_k = {r['material.conductivity_w_per_m_k']}\n"
    if r['sink.capacity_j_per_k']:
        s += (f"\n[sink]\nkind = \"lumped\"\ncapacity_j_per_k = {r['sink.capacity_j_per_k']}\n"
              f"conductance_to_ambient_w_per_k = {r['sink.conductance_to_ambient_w_per_k']}\n")
    (out / f'plant{n}.toml').write_text(s)
    spread = float(r['paper-pi_maxmin_transient_k'])
    print(n, f'{0.45 * spread:.4f}', f'{spread:.5f}')
