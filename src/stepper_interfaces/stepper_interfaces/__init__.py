"""The topic contract of the graph, parameter declarations, CDR codecs and node helpers."""
