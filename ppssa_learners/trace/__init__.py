"""This project's trace learners: ``"trace-eb"`` (:mod:`.empirical_bayes`, the default) and the first one, ``"trace"`` (:mod:`.learner`)."""
