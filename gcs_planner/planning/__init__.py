"""PURE planning: encoding, smoothing, cost, optimisers, cooperation, emergency replanning."""
