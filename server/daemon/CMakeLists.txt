# mozardd: the localization daemon (see docs/api.md).
