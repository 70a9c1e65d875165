"""camnet's scenarios, one package each (coverage, tracking, stereo): a
scenario's config, world side, robot side, messages, recorder, report and
experiments, behind `camnet.runtime.scenario.Scenario`. `camnet.registry`
maps a config's `scenario = "..."` to the package's `SCENARIO`."""
