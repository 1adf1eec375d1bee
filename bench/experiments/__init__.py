"""Studies of the model: each writes a result that a docs/notebook/ entry cites."""
