"""The statistics a report rests on, as pandas frames: censoring-aware tables and bootstrap
intervals, paired comparisons on matched episodes, ablation factors, fault families,
the value of communication, and the source paper's claims."""
