apiVersion: apps/v1
kind: Deployment
metadata:
  name: recorder
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: recorder}
    spec:
      containers:
        - name: recorder
          image: bikvil/recorder:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["python", "-m", "bikvil_recorder"]
          env:
            - {name: BIKVIL_SERVICE, value: recorder}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tcp/bikvil-router.bikvil.svc.cluster.local:7447"}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: mcap}
