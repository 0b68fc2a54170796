"""int16 fixed point: a model of FPGA LUT arithmetic (docs/fixed-point.md).

- ``formats``: the formats (mirrored in csrc/hdpg_q15.h), the cosine table and
  the generator of csrc/q15_table.c;
- ``golden``: the NumPy golden model the C kernels (``hdpg._q15``) match bit
  for bit, the act path and the critic update;
- ``quantize``: choosing exponents and quantising a float model (and the
  int16 training's conversions);
- ``policy``: ``QuantizedPolicy``, an int16 policy for inference;
- ``synthetic``: ``random_model``, a float model with trained-like magnitudes.
"""
