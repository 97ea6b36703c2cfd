"""Per world: trace-eb vs the best other method on the issue's targets."""
import csv, sys, collections
rows = list(csv.DictReader(open(sys.argv[1])))
by = collections.defaultdict(dict)
for r in rows: by[(r['world'], int(r['budget']))][r['method']] = r
NEW = "trace-eb"
f = lambda x: float('inf') if x in ('', 'None') else float(x)
worlds = list(dict.fromkeys(r['world'] for r in rows))
print("| world | SR@50 eb / best other | SR@200 | SR@1000 | top-stay (eb / best other / best semi / best reward-only), largest budget | cum@200 eb / lowest | targets |")
print("|---|---|---|---|---|---|---|")
for w in worlds:
    budgets = sorted(b for (ww, b) in by if ww == w)
    cells, ok = [], []
    for b in (50, 200, 1000):
        if b not in budgets: cells.append("–"); continue
        d = by[(w, b)]; eb = f(d[NEW]['simple_regret'])
        other = min((f(v['simple_regret']), m) for m, v in d.items() if m != NEW)
        lo, hi = f(d[NEW]['simple_regret_ci95_low']), f(d[NEW]['simple_regret_ci95_high'])
        tol = 0.05 if b == 50 else 0.01
        good = eb <= other[0] + tol
        ok.append(good)
        cells.append(f"{eb:.3f} / {other[0]:.3f} {other[1]}" + ("" if good else " ✗"))
    B = budgets[-1]; d = by[(w, B)]
    stay = lambda m: f(d[m]['episodes_to_top_stay_median']) if m in d else float('inf')
    semi = min((stay(m), m) for m in d if m.startswith(('cucb', 'cts')))
    reward = min([(stay(m), m) for m in d if m in ('ucb1', 'thompson', 'egreedy')] or [(float('inf'), '-')])
    other = min((stay(m), m) for m in d if m != NEW)
    fs = lambda x: ">" + str(B) if x == float('inf') else f"{x:g}"
    d2 = by[(w, 200)] if (w, 200) in by else d
    cum = f(d2[NEW]['cumulative_regret']); low = min((f(v['cumulative_regret']), m) for m, v in d2.items())
    okcum = cum <= 1.1 * low[0]
    print(f"| {w} | " + " | ".join(cells) + f" | {fs(stay(NEW))} / {fs(other[0])} {other[1]} / {fs(semi[0])} / {fs(reward[0])} | {cum:.1f} / {low[0]:.1f} {low[1]}" + ("" if okcum else " ✗") + f" | {'met' if all(ok) and okcum else 'not met'} |")
