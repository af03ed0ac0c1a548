"""The chain-of-spheres fibre method of thesis Part II (ch. 2-4)."""
