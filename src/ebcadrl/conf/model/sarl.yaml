# SARL-style value network (paper §3.2) with the entity-type one-hot (EB-CADRL): the defaults of
# ModelConfig (ebcadrl/models/factory.py).
