"""HDC regression critic: V(S) = (cos P·M_re + sin P·M_im)/D (paper eqs. 4-6), fitted to a
batch by passes of eq. 6 in C (csrc/learn.c, through hdpg/update.py), which writes
``master`` in place."""
import numpy as np


class Critic:
    """The complex model hypervector M = M_re + i·M_im, zero-initialised.

    As for every critic (hdpg/q15/backend.py's Q15Critic too): ``master`` is the pair
    of arrays the update writes in place and a forward pass reads (here float32 M_re,
    M_im), and ``M_re``, ``M_im`` are the float32 values of M as a copy the caller
    owns."""

    def __init__(self, D):
        self.D = int(D)
        self.master = (np.zeros(self.D, np.float32), np.zeros(self.D, np.float32))

    @property
    def M_re(self):
        return self.master[0].copy()

    @property
    def M_im(self):
        return self.master[1].copy()

    def attach(self, M_re, M_im):
        """Use these arrays as the master copy (a worker process's shared memory)."""
        self.master = (M_re, M_im)

    def set_M_re(self, values):
        self.master[0][:] = values

    def set_M_im(self, values):
        self.master[1][:] = values
