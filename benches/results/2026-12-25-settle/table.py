"""The report's table from the run's JSON summaries: python3 table.py DIR."""
import json
import pathlib
import sys

out = pathlib.Path(sys.argv[1])
print("| run | landmarks | samples | share settled | settling s | every sample searched s | exact s "
      "| agreement | differing pixels | searches' share of level |")
print("|---|---|---|---|---|---|---|---|---|---|")
for f in sorted(out.glob("*.json")):
    try:
        r = json.loads(f.read_text())
    except json.JSONDecodeError:
        continue
    if "settled_samples" not in r:
        continue
    t = r["seconds"]["frame"]
    a = r.get("agreement_frame") or {}
    e = r.get("exact_frame_seconds")
    # Of the samples classified (a chunk is classified before compositing, so past an early
    # termination too): settled, or interpolated and searched.
    share = r["settled_samples"] / max(r["settled_samples"] + r["interpolated_samples"], 1)
    fmt = lambda x: "–" if x is None else f"{x:.3f}"
    print(f"| {f.stem} | {r['landmarks']} | {r['samples']} | {share:.3f} | {t:.3f} | "
          f"{fmt(a.get('seconds'))} | {fmt(e)} | {r.get('sample_agreement') or '–'} | "
          f"{fmt(r.get('differing_pixel_share_vs_exact'))} | "
          f"{r['tree_scan']['share_of_level']:.3f} |")
