# Sweeps in parallel on this machine through the joblib launcher (pip install 'paint_rl[launchers]'):
#   python train.py -m hydra/launcher=local seed=0,1,2
# (hydra/launcher=joblib works as well, with joblib's defaults: one job per core.)
defaults:
  - joblib

n_jobs: 2               # runs at once; each run also uses torch's threads (set threads= to share cores)
backend: loky           # separate processes: each run has its own torch and env
