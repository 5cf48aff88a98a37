"""The operator HMI (issue 12, section 2): ``runtime_py hmi`` serves a page that
shows the platform live and commands it, through a :class:`source.TelemetrySource`."""
