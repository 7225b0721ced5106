"""What the studies' reports share (experiments/<study>/report.py keeps only its hypotheses and verdicts).

- `vil.report.pooled`: a table's rows and cells pooled over training seeds: successes per method and
  view, the best mechanisms, grid curves, each method's compute cost, feature-ablation counts, and
  the archive of cells that outlives a machine's sweep folders.
- `vil.report.paired`: per-trial records read from cell folders (`<cell>/eval/...`) and from the
  report's own archived JSON, paired on their evaluation seeds (exact McNemar,
  `vil.evaluate.stats.compare_cells`): method against method, a policy against its own feature
  ablation, and viewpoint-grid tables.
"""
