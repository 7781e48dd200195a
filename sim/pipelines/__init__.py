"""The experiment pipelines on top of the simulator core: collection, relabelling, closed-loop evaluation, metrics and reports, job backends, recordings."""
