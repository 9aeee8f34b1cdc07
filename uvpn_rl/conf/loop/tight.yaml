# @package _global_
# The think-act-learn loop of the paper (the defaults): plan-driven collection, persistent pruning, failures as
# negatives of the local metric.
