"""The board link, the PC's side (docs/link.md): the codec (``codec``), an asyncio
client (``client``) and the messages' authentication and key file (``auth``)."""
