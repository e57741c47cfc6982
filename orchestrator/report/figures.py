"""What every figure of the report shares: a colour per strategy and the PNG a figure becomes
(orchestrator/report/document.py's Sec. 4 figures, orchestrator/report/johansson.py's Fig. 8)."""
from __future__ import annotations

import io

COLOURS = {"unc": "tab:blue", "ru": "tab:orange", "rug": "tab:red", "random": "tab:green",
           "roundrobin": "tab:purple", "oracle": "0.45"}


def png(fig) -> bytes:
    """The figure as PNG bytes (110 dpi, tight), drawn on the Agg canvas (no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()
