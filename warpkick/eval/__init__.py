"""`python -m warpkick.eval`: the paper's evaluation protocols, metrics, heatmaps and tables."""
