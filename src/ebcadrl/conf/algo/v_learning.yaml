# The paper's settings (§3.3, Implementation details): the defaults of AlgoConfig (ebcadrl/config.py).
