"""Issue 15's uniformity goal per plant for a controller swept alone:
its columns in SUMMARY against the paper PI's in ../mpc/summary.csv (the
same seeds: the same plants and noise).

    python3 count.py SUMMARY NAME [-v] [--pi PI_SUMMARY]

NAME is the controller file's stem (the summary's column prefix);
--pi takes the PI's columns from PI_SUMMARY instead (SUMMARY itself when
the sweep ran the PI beside it, as ../fine/ does). Prints
the plants, how many are stable, how many have the transient max - min at
most half the PI's, the ITAE at most 1.10 x the PI's, and both (the goal);
-v lists the plants that miss it as (run, spread ratio, ITAE ratio)."""
import csv
import pathlib
import sys

here = pathlib.Path(__file__).resolve().parent
pi_path = sys.argv[sys.argv.index('--pi') + 1] if '--pi' in sys.argv else here.parent / 'mpc' / 'summary.csv'
ref = {r['seed']: r for r in csv.DictReader(open(pi_path))}
path, name = sys.argv[1], sys.argv[2]
n = ok = spread_ok = itae_ok = stable = 0
fails = []
for r in csv.DictReader(open(path)):
    if r.get(f'{name}_itae', '') == '':
        continue
    p = ref[r['seed']]
    n += 1
    s = float(r[f'{name}_maxmin_transient_k']) / float(p['paper-pi_maxmin_transient_k'])
    i = float(r[f'{name}_itae']) / float(p['paper-pi_itae'])
    stable += r[f'{name}_stable'] == 'true'
    spread_ok += s <= 0.5
    itae_ok += i <= 1.1
    if s <= 0.5 and i <= 1.1:
        ok += 1
    else:
        fails.append((int(r['run']), round(s, 3), round(i, 3)))
print(f'{name}: {n} plants, stable {stable}, max - min <= 0.5 x PI: {spread_ok}, '
      f'ITAE <= 1.1 x PI: {itae_ok}, both (the goal): {ok}')
if '-v' in sys.argv:
    print(sorted(fails, key=lambda f: f[2]))
