"""Procedural scene descriptions (numpy and scipy only; sim/ turns them into MuJoCo worlds)."""
