"""Small helpers every layer may use (they import nothing else from rap): atomic files, annotated heatmaps."""
