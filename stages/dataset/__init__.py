"""Dataset family: stage ``dataset.balance`` (SPEC §7, thesis §3.3.2).

Stage:
- ``dataset.balance`` — ``balancing``: Psi filter, positivity-rate adjustment over beta,
  uniform (phi, beta) sub-sampling; one unit per balanced view and split.
"""
