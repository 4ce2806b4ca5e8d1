"""Small numerical helpers shared by the assembly code."""
import numpy as np


def sum_by(index, w, size):
    """out[i] = Σ w[index == i] for i < size (np.bincount, complex-safe for complex-step checks)."""
    if np.iscomplexobj(w):
        return np.bincount(index, w.real, size) + 1j * np.bincount(index, w.imag, size)
    return np.bincount(index, w, size)
