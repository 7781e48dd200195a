"""Privileged knowledge read off the ground-truth map: the expert planner and the map's success field. Evaluation, collection and labels only."""
