"""Lines of sight: the seen rule, target and roof samples, the LOS models, the paper's costs."""
