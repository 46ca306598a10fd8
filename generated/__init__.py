"""The generated model (C source, CasADi serialisation, MANIFEST.json): written by
`maryland generate` from derive/, read by `runtime.model`. Do not edit the artefacts."""
