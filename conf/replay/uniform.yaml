kind: uniform
size: 20000               # replay memory (Table 2)
