"""Parameter spaces: the domain and box of each leaf of a parameter pytree, and the
unconstrained coordinates a search moves in (`ParamSpace`, `Positive`, `Real`)."""
