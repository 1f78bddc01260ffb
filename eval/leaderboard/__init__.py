"""EPDMS leaderboard: score a submission against a scene set the way NavSim's scripts do.

``evaluate`` (scene index, EC pairing, process pool), ``scoring`` (one token: eval.pdm.score + PDMS v1 parts +
explanations), ``raw`` and ``checks`` (lenient reading and submission checks), ``rows`` and ``navsim_csv``
(NavSim's score CSV), ``stages`` (two-stage aggregation), ``summary`` (the paper's table), ``output`` (the files),
``results_dir`` (the results manifest and who may write ``--out``) and ``commands`` (``dreamerad evaluate``).
Sits above ``eval.pdm`` and ``dreamerad_data``; nothing below imports it.
"""
