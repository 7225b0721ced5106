# No visual alignment: frames reach the policy as recorded / rendered (the paper's simulation table).
name: none
segmenter: null
inpainter: null
