"""Fixtures shared by the test files."""
import pytest


@pytest.fixture
def drawn_axes(monkeypatch):
    """The Axes of every figure hdpg makes with ``plt.subplots`` while the test runs (a
    list, filled as they are made); skips without matplotlib."""
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt
    drawn, real = [], plt.subplots

    def spy(*a, **k):
        fig, axes = real(*a, **k)
        drawn.append(axes)
        return fig, axes
    monkeypatch.setattr(plt, "subplots", spy)
    return drawn
