"""Layer 0, rendering: the stroke rasteriser, brushes, media (canvas backends, MyPaint) and stroke lists."""
