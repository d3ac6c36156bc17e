"""b-CAP protocol, DENSO RC8 client, streaming driver-bridge node and the fake RC8 controller."""
