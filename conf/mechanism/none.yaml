# @package _global_
# No robustness mechanism (experiments/robustness/): the experiment as it is.
mechanism:
  name: none
  tag: ""        # appended to the run folder's experiment name
