"""Visual memory (Sec. 3.2, 3.4.1): one particle filter per landmark, and its service."""
