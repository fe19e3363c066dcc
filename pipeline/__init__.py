"""The pipeline's stages: what each command does to a file, one module per stage (cli calls one function each).
"""

