"""Measures of one trial: pure functions of its event log, no I/O. The pick & place score
(`scoring`, Sec. 4) and Johansson's metrics (`johansson`, Sec. 5.2: phases, fixation
sequences, the Levenshtein distance to the human sequence)."""
