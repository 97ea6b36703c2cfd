"""The paper's learners: zero-order (``"zo"``) and first-order (``"fo"``) value decompositions."""
