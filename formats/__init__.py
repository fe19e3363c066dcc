"""Files and wires, by medium: MCAP (mcap/), the serial framings (wire/), tables (tables/), and their errors."""
