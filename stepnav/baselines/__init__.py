"""The baselines, in the same stack as StepNav: the same encoder, observation, data and plan
format, so that only the method differs. One module per method; ``common`` holds the shared
context encoder and ``policy`` the one inference wrapper they all use."""
