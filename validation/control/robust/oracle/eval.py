"""The table of README.md's "designed on the plant" section, from run.sh's
JSON in DIR: per plant, the paper PI's ITAE and transient max - min there
(checked against the sweep's), and each design's ratios to them.

    python3 eval.py DIR RUN [RUN ...]
"""
import csv
import json
import pathlib
import sys

here = pathlib.Path(__file__).resolve().parent
ref = {int(r['run']): r for r in csv.DictReader(open(here.parent / 'mpc' / 'summary.csv'))}
d = pathlib.Path(sys.argv[1])
print('| run | band, K | PI ITAE (sweep) | PI max - min, K (sweep) | sweep\'s MPC: ITAE / PI, max - min / PI '
      '| nominal design, plant\'s band | designed on the plant |')
print('|---|---|---|---|---|---|---|')
met = {'sweep': 0, 'nominal': 0, 'oracle': 0}
for n in [int(x) for x in sys.argv[2:]]:
    r = ref[n]
    o = json.load(open(d / f'oracle{n}.json'))['controllers']
    pi = o['paper-pi']
    nom = json.load(open(d / f'nominal{n}.json'))['controllers'][f'nominal{n}']
    ora = o[f'oracle{n}']
    band = 0.45 * float(r['paper-pi_maxmin_transient_k'])

    def pair(itae, spread, key):
        i, s = itae / pi['itae'], spread / pi['maxmin_transient_k']
        met[key] += i <= 1.1 and s <= 0.5
        return f"{i:.3f}, {s:.3f}" + (' **met**' if i <= 1.1 and s <= 0.5 else '')

    print(f"| {n} | {band:.3f} | {pi['itae']:.0f} ({float(r['paper-pi_itae']):.0f}) "
          f"| {pi['maxmin_transient_k']:.3f} ({float(r['paper-pi_maxmin_transient_k']):.3f}) "
          f"| {pair(float(r['mpc-band-early_itae']), float(r['mpc-band-early_maxmin_transient_k']), 'sweep')} "
          f"| {pair(nom['itae'], nom['maxmin_transient_k'], 'nominal')} "
          f"| {pair(ora['itae'], ora['maxmin_transient_k'], 'oracle')} |")
print(f"\nmet: sweep's MPC {met['sweep']}, nominal design with the plant's band {met['nominal']}, "
      f"designed on the plant {met['oracle']} (of {len(sys.argv) - 2})")
