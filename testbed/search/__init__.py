"""Worst-case fault search: find a fault schedule that breaks a policy, then shrink it.

``space`` says which schedules the search may build (families of timed fault events under
a budget), ``spec`` reads a break file, ``harm`` plays schedules on paired episodes and
says how much they hurt, ``run`` drives an optimiser over the space, ``shrink`` removes
and weakens events while the damage stays significant, ``store`` keeps every evaluation
so a search resumes, and ``report`` writes the folder's figures and summary.
"""
