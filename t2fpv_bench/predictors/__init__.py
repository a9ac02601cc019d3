"""Built-in trajectory predictors (plugins of kind ``predictor``)."""
