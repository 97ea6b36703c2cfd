"""Reference learners: plain bandits over orderings, Optuna's TPE, Stable-Baselines3 on the meta-env."""
