"""The world as environments: PettingZoo's parallel and AEC forms (``search_track``, versioned as
``uav_search_track_v0``), wrappers in PettingZoo's style (``wrappers``), and SB3's vector env over
SuperSuit (``vec_env``)."""
