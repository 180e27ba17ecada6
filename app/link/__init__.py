"""The robot link: wire codec, params service, link rules; transports as adapters (zenoh/)."""
