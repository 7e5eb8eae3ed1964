"""learn: the RGB-D autoencoder, the Transformer weight estimator, training and closed-loop evaluation.

Not built yet: it arrives with the estimator issue. The package exists so that installation and
imports are stable from the start.
"""
