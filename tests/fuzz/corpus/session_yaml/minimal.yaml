format_version: 1
name: s
