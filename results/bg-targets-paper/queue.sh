# Sourced by resume.sh and sync.sh: issue 16's item-3b sweeps at the `medium` profile, in the
# order they run (sweeps/<name>.toml; rows in runs/<name>-medium, copied to results/<name>-medium).
medium_sweeps=(case-meal case-compression robustness-labels robustness-negated case-meal-high-lambda case-compression-high-lambda robustness-noise strategies)
