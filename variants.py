"""The variants of HRL that the diagnosis of its short cycles trains (README, "Why HRL short-cycles").

Each is one ``hvac_hrl.register`` call: the paper's HRL with one thing changed, named for it. They are in
group "ablation": ``reproduce.py`` trains them only when ``--agents`` names them (``--agents ablation`` names
them all). Importing this module registers them; reproduce.py and hvac_hrl.py's command line do.
"""
