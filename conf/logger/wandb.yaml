backend: wandb
mode: offline     # offline (default: no account, no network) | online | disabled
project: gamfq_trl
