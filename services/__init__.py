"""gazelab package."""
