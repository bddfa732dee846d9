"""Project tools: the notebook builder (``python -m tools.notebooks``)."""
