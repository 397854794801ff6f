"""LPV models: grid LPV, tensor-product transformation, polytopes."""
