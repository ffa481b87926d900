"""Studies over the compiled sweep: `isg-hil study lookahead` (`lookahead.py`, `lookahead_figure.py`)."""
