"""DexCompose's primitive skill library: Task-A (retention) and Task-B (interaction) skill
environments, their privileged scripted experts, and the frozen base policies trained on the
experts' demonstrations (issue 27)."""
