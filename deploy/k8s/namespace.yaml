apiVersion: v1
kind: Namespace
metadata:
  name: bikvil
  labels:
    app.kubernetes.io/part-of: bikvil
