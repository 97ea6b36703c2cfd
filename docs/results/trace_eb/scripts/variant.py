import sys, runpy
from ppssa_learners.trace import empirical_bayes as eb
for kv in sys.argv[1].split(","):
    k, v = kv.split("=")
    old = getattr(eb, k)
    setattr(eb, k, type(old)(v))
sys.argv = [sys.argv[2]] + sys.argv[3:]
runpy.run_path(sys.argv[0], run_name="__main__")
