"""Pipeline stages: one module per stage, each a command and a DVC stage; stages talk through files."""
