# The gait library: when a config names no gait, load_config takes the one designed for the
# speed closest to x_d(t)'s mean over the trial (a config's own `gait:` always wins).
# walk_*.yaml were designed by `nao-lab plan-gait` (their headers give the command and the
# margins check-gait finds); 0.04 m/s keeps the default gait of tools/design_gait.py.
gaits:
  - {file: walk_0.02_m_s.yaml, speed_m_s: 0.02}
  - {file: walk_0.03_m_s.yaml, speed_m_s: 0.03}
  - {file: default.yaml, speed_m_s: 0.04}
  - {file: walk_0.05_m_s.yaml, speed_m_s: 0.05}
  - {file: walk_0.06_m_s.yaml, speed_m_s: 0.06}
