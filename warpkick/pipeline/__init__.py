"""The paper's pipeline as resumable steps with gates and budgets (`python -m warpkick.pipeline`)."""
