"""Matplotlib figures. One module per area; functions take results and return a Figure.

The Agg backend is used so figures render without a screen.
"""

import matplotlib

matplotlib.use("Agg")
