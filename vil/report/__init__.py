"""What the studies' reports share (experiments/<study>/report.py keeps only its hypotheses and verdicts).
`vil.report.pooled` pools a table's rows and cells over training seeds (successes per method and view,
the best mechanisms, grid curves, each method's compute cost, feature-ablation counts, and the archive
of cells that outlives a machine's sweep folders); `vil.report.paired` reads per-trial records from cell
folders and from a report's own archived JSON and pairs them on their evaluation seeds (exact McNemar,
vil.evaluate.stats.compare_cells): method against method, a policy against its own feature ablation, and
viewpoint-grid tables. The studies and their reports: docs/sweeps.md."""
