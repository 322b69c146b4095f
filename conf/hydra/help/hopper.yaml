# --help of every entry point (conf/config.yaml selects it): the config groups with their options,
# the most used keys with their type (hopper_rl/schema.py) and the value this command would use
# (overrides on the same command line included), then Hydra's flags. Built by the resolvers in
# hopper_rl/schema.py, so it follows conf/ and the schemas.
app_name: hopper_rl.${hydra.job.name}
header: "python -m ${hydra.help.app_name} [KEY=VALUE ...] [GROUP=OPTION ...] [+exp=NAME] [--cfg job] [-m]"
footer: |-
  Every group and key, with its type and default: the documentation's Configuration page (docs/config.md).
  The whole composed config: python -m ${hydra.help.app_name} [OVERRIDES] --cfg job
  Powered by Hydra (https://hydra.cc); --hydra-help shows Hydra's own help.
template: |-
  ${hydra.help.header}

  == Config groups: GROUP=OPTION (+GROUP=OPTION for exp, preset and budget, which add to the config) ==
  ${hopper_help_groups:}

  == Most used keys: KEY=VALUE (type: value now) ==
  ${hopper_help_keys:}

  == Flags ==
  $FLAGS_HELP

  ${hydra.help.footer}
